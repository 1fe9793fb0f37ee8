// Where the app lives on this site. Behind a proxy that serves it under a prefix
// (`serve --root-path /ms`), every request and link must carry that prefix: the page names it
// once in <meta name="root-path"> (empty at the site root), and scripts build URLs with url().
// The API's *_url fields (video_url, poster_url) are app paths like every other: pass them
// through url() too, as a client of the OpenAPI `servers` entry would.
export const rootPath =
  (document.querySelector('meta[name="root-path"]')?.content || "").replace(/\/+$/, "");

// "/clips/3/segment" -> "/ms/clips/3/segment". Only app paths: a full URL would be a mistake.
export function url(path) {
  if (typeof path !== "string" || !path.startsWith("/") || path.startsWith("//")) {
    throw new Error(`url() takes an app path starting with one "/": ${path}`);
  }
  return rootPath + path;
}

// The JSON API's own prefix, under the root.
export const apiUrl = (path) => url(`/api/v1${path}`);
